# SPDX-License-Identifier: Apache-2.0
"""The recorder's raw subscriptions: subscribe, follow the graph, hand CDR bytes on.

For the contract topics the type and the publishers' QoS are known in advance
(:data:`CONTRACT_TOPICS`, :mod:`.qos`), so they are subscribed at construction, before any
publisher exists: a simulator started later is matched before it publishes its first
message.  Every topic is also checked on a discovery timer against the graph
(``get_publishers_info_by_topic``): a topic of unknown type is subscribed as soon as a
publisher appears, and a subscription whose type or QoS does not fit the publishers (a
best-effort foreign ``odom``, say) is re-created with :func:`~.qos.adapt_qos`, as rosbag2
does.  The offered profiles go into the bag's channel metadata and metadata.yaml.

Each message is handed to ``on_message(topic, data, stamp_ns)`` as the CDR bytes rclpy
took (``raw=True``), with ``header.stamp`` [ns] read from the bytes for types whose first
field is a std_msgs/Header (else None); nothing is deserialised on the way.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.subscription import Subscription

from ...bags import BagError
from ...bags.cdr import header_stamp_ns
from ...bags.reader import message_class
from ...model import contract as topic
from ...model.contract import TOPIC_TYPES
from ..frames import tf_message_type
from ..qos import (
    CLOCK_QOS,
    CMD_VEL_QOS,
    DESCRIPTION_QOS,
    EPISODE_QOS,
    ODOM_QOS,
    RECORD_DEPTH,
    SENSOR_QOS,
    STATUS_QOS,
    TF_QOS,
    TF_STATIC_QOS,
    adapt_qos,
    qos_compatible,
)

__all__ = [
    "CONTRACT_TOPICS",
    "KNOWN_TOPICS",
    "OPTIONAL_FOR_READY",
    "VIEW_TOPICS",
    "RecordedTopic",
    "RecordedTopics",
    "expand_names",
]

#: Contract topics (relative names, :mod:`braitenberg_ros.model.contract`): type and the
#: QoS their publishers offer.  ``cmd_vel_stamped`` holds the answers that drove each
#: lockstep step; ``episode_end`` and ``scenario`` what the simulator knows of the run.
CONTRACT_TOPICS: dict[str, tuple[str, QoSProfile]] = {
    name: (TOPIC_TYPES[name], qos)
    for name, qos in (
        (topic.SENSOR_LEFT, SENSOR_QOS),
        (topic.SENSOR_RIGHT, SENSOR_QOS),
        (topic.CMD_VEL, CMD_VEL_QOS),
        (topic.CMD_VEL_STAMPED, CMD_VEL_QOS),
        (topic.ODOM, ODOM_QOS),
        (topic.EPISODE, EPISODE_QOS),
        (topic.EPISODE_END, EPISODE_QOS),
        (topic.SCENARIO, STATUS_QOS),
        (topic.CLOCK, CLOCK_QOS),
    )
}

#: Contract topics a recorder need not see a publisher of before it says ready: the
#: controller's (any controller may answer, and only on ``cmd_vel_stamped``); whichever of
#: them appears in the graph is still matched before ``~/ready`` (``all_matched``).
OPTIONAL_FOR_READY = frozenset({topic.CMD_VEL, topic.CMD_VEL_STAMPED})

#: The robot for viewers (:mod:`..simulator.tf_output`): recorded by default, but no
#: publisher is waited for (``publish_tf`` may be off); /tf only where tf2_msgs imports.
VIEW_TOPICS: dict[str, tuple[str, QoSProfile]] = {
    **(
        {
            "/tf": ("tf2_msgs/msg/TFMessage", TF_QOS),
            "/tf_static": ("tf2_msgs/msg/TFMessage", TF_STATIC_QOS),
        }
        if tf_message_type()[0] is not None
        else {}
    ),
    "robot_description": ("std_msgs/msg/String", DESCRIPTION_QOS),
}
#: Other topics whose type and QoS are known (the visualizer's, :mod:`..visualizer`):
#: subscribed at construction when asked for, never waited for.
KNOWN_TOPICS: dict[str, tuple[str, QoSProfile]] = {
    **VIEW_TOPICS,
    "stimulus/grid": ("nav_msgs/msg/OccupancyGrid", STATUS_QOS),
    "stimulus/markers": ("visualization_msgs/msg/MarkerArray", STATUS_QOS),
    "vehicle/markers": ("visualization_msgs/msg/MarkerArray", ODOM_QOS),
    "path": ("nav_msgs/msg/Path", ODOM_QOS),
}

#: ``on_message(topic, cdr_bytes, header_stamp_ns_or_None)``.
MessageHook = Callable[["RecordedTopic", bytes, "int | None"], None]


@dataclass
class RecordedTopic:
    """One recorded topic: its subscription and what is known of its publishers."""

    name: str  # fully qualified
    type_name: str | None = None
    qos: QoSProfile | None = None
    sub: Subscription | None = None
    stamped: bool = False
    contract: bool = False
    required: bool = False  # a contract topic whose publisher must be matched for ~/ready


def _has_header(msg_class: type) -> bool:
    fields = msg_class.get_fields_and_field_types()
    first = next(iter(fields.items()), (None, None))
    return first[1] == "std_msgs/Header"


def expand_names(names: Iterable[str], namespaces: Iterable[str]) -> list[str]:
    """Relative ``names`` in each of ``namespaces`` (none: left relative); absolute once."""
    spaces = ["/" + ns.strip("/") if ns.strip("/") else "" for ns in namespaces]
    out: list[str] = []
    for name in names:
        if name.startswith("/") or not spaces:
            out.append(name)
        else:
            out.extend(f"{ns}/{name}" for ns in spaces)
    return out


def _contract_qos(profile: QoSProfile) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=profile.reliability,
        durability=profile.durability,
    )


class RecordedTopics:
    """The raw subscriptions of a recorder node.

    Parameters
    ----------
    node : rclpy.node.Node
        The recorder (names resolve in its namespace).
    names : iterable of str
        Topics to record (relative or absolute; duplicates once).
    on_message : callable
        ``on_message(topic, data, stamp_ns)`` for every message taken.
    """

    def __init__(self, node: Node, names: Iterable[str], on_message: MessageHook) -> None:
        self._node = node
        self._on_message = on_message
        self.topics: dict[str, RecordedTopic] = {}
        for raw in names:
            name = node.resolve_topic_name(raw)
            self.topics.setdefault(name, RecordedTopic(name))
        contract = {node.resolve_topic_name(k): k for k in CONTRACT_TOPICS}
        known = {
            node.resolve_topic_name(k): v for k, v in {**KNOWN_TOPICS, **CONTRACT_TOPICS}.items()
        }
        for t in self.topics.values():
            if t.name in known:
                type_name, qos = known[t.name]
                t.contract = t.name in contract
                t.required = t.contract and contract[t.name] not in OPTIONAL_FOR_READY
                self._subscribe(t, type_name, _contract_qos(qos))

    def _subscribe(self, t: RecordedTopic, type_name: str, qos: QoSProfile) -> None:
        if t.sub is not None:
            self._node.destroy_subscription(t.sub)
            t.sub = None
        try:
            cls = message_class(type_name)
        except BagError as exc:
            self._node.get_logger().error(
                f"cannot record {t.name}: message type {type_name!r} not importable ({exc})",
                throttle_duration_sec=10.0,
            )
            return
        t.type_name, t.qos, t.stamped = type_name, qos, _has_header(cls)
        hook = self._on_message
        if t.stamped:

            def on_raw(data: bytes) -> None:
                hook(t, data, header_stamp_ns(data))

        else:

            def on_raw(data: bytes) -> None:
                hook(t, data, None)

        t.sub = self._node.create_subscription(cls, t.name, on_raw, qos, raw=True)

    def discover(self, recorded_type: Callable[[str], str | None]) -> None:
        """Subscribe to topics that appeared; adapt subscriptions to their publishers.

        ``recorded_type(topic)`` is the type a topic is already stored with in the bag
        (None if not yet): publishers of another type are then not recorded.
        """
        log = self._node.get_logger()
        for t in self.topics.values():
            infos = self._node.get_publishers_info_by_topic(t.name)
            if not infos:
                continue
            types = sorted({i.topic_type for i in infos})
            type_name = t.type_name if t.type_name in types else types[0]
            if len(types) > 1:
                log.warning(
                    f"{t.name} has publishers of several types {types}: recording {type_name}",
                    throttle_duration_sec=10.0,
                )
            stored = recorded_type(t.name)
            if stored is not None and type_name != stored:
                log.warning(
                    f"{t.name} is now published as {type_name}, but was recorded as "
                    f"{stored}: its new messages are not recorded",
                    throttle_duration_sec=10.0,
                )
                continue
            offered = [i.qos_profile for i in infos if i.topic_type == type_name]
            if t.sub is None or t.type_name != type_name or not qos_compatible(t.qos, offered):
                if t.sub is not None:
                    log.warning(
                        f"re-subscribing {t.name} [{type_name}] with a QoS compatible "
                        "with its publishers"
                    )
                self._subscribe(t, type_name, adapt_qos(offered))

    def publishers(self, t: RecordedTopic) -> list:
        """List the graph's publishers of ``t`` with the type it is subscribed as."""
        return [
            i
            for i in self._node.get_publishers_info_by_topic(t.name)
            if i.topic_type == t.type_name
        ]

    def matched(self) -> dict[str, int]:
        """Per topic, the publishers its subscription is matched with (our side)."""
        return {
            name: t.sub.get_publisher_count() if t.sub is not None else 0
            for name, t in self.topics.items()
        }

    def all_matched(self) -> bool:
        """Every topic subscribed and matched with every publisher the graph shows."""
        for t in self.topics.values():
            if t.sub is None or t.sub.get_publisher_count() < len(self.publishers(t)):
                return False
        return True
