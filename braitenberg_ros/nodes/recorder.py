# SPDX-License-Identifier: Apache-2.0
"""The recorder node: raw subscriptions -> a rosbag2-compatible MCAP bag.

``ros2 run braitenberg_ros recorder --ros-args -p output:=runs/bag1 [--params-file SCENARIO]``

Records the contract topics (default: ``sensors/left``, ``sensors/right``, ``cmd_vel``,
``odom``, ``episode`` resolved in the node's namespace, plus ``/clock``) through *raw*
subscriptions: rclpy hands the CDR bytes over and they go to disk unchanged
(:class:`braitenberg_ros.bags.BagWriter`); nothing is deserialised on the way.

Types and QoS
    For the contract topics the type and the publishers' QoS are known in advance
    (:mod:`.qos`), so they are subscribed at construction, before any publisher exists:
    a simulator started later is matched before it publishes its first message.  Every
    topic is also checked on a steady-clock discovery timer against the graph
    (``get_publishers_info_by_topic``): a topic of unknown type is subscribed as soon as a
    publisher appears, and a subscription whose type or QoS does not fit the publishers
    (e.g. a best-effort foreign ``odom``) is re-created with a compatible profile, as
    rosbag2 does: reliable only if every publisher is reliable, transient local only if
    every publisher is (the latched ``episode`` topic).  The offered profiles go into the
    bag's channel metadata and metadata.yaml.

Times
    ``log_time`` is the node clock when the message is taken (``use_sim_time:=true``: the
    simulator's ``/clock``); ``publish_time`` is the message's ``header.stamp`` for types
    whose first field is a ``std_msgs/Header`` (read from the CDR bytes), else log time.

Durability
    Chunks are finished on a time bound (``flush_interval``, also while idle, from a steady
    timer), so a SIGKILL loses at most about that much; ``braitenberg recover`` (or
    :func:`braitenberg_ros.bags.recover_bag`) restores every complete chunk.  SIGINT and
    SIGTERM finish the bag (summary, footer, metadata.yaml): rclpy's signal handlers for
    both are installed and shut the context down, which ends the spin; ``main`` then
    closes the bag.

Readiness (``~/ready``, diagnostic_msgs/msg/DiagnosticArray, latched)
    A publisher seeing the recorder as matched does not mean that the recorder's
    subscription has matched that publisher yet (DDS discovery completes each side on its
    own; a reliable, volatile reader ignores samples from a writer it does not know yet).
    So the recorder reports its *own* side: one status whose key/values are every recorded
    topic and the number of publishers its subscription is matched with
    (``Subscription.get_publisher_count()``), re-published (latched) whenever a count
    changes (checked every :data:`READY_PERIOD`).  Whoever starts publishers waits until
    the counts cover them (and its own publishers see the recorder) before publishing.

In-process use (e.g. with :func:`braitenberg_ros.nodes.runner.run`)::

    rec = RecorderNode(output="runs/bag1", context=ctx, parameter_overrides=overrides)
    assert rec.ready()            # contract topics are subscribed at construction
    res = run(scenario, 10, context=ctx, extra_nodes=[rec])
    assert res.drained            # run() spun until rec.received_all(res.published)
    counts = rec.close()          # {"/odom": 10010, ...}; the bag is finished
"""

from __future__ import annotations

import importlib
import struct
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from .. import __version__
from ..bags import BagError, BagExistsError, BagWriter
from ..model.scenario import (
    RUNTIME_PARAMS,
    SCENARIO_PARAMS,
    TYPED_SECTIONS,
    Scenario,
    ScenarioError,
    load_scenario,
)
from ._main import spin_node
from .params import _given_overrides
from .qos import CLOCK_QOS, CMD_VEL_QOS, EPISODE_QOS, ODOM_QOS, SENSOR_QOS, STATUS_QOS

__all__ = [
    "CONTRACT_TOPICS",
    "DEFAULT_TOPICS",
    "READY_TOPIC",
    "RecorderError",
    "RecorderNode",
    "main",
]

#: Topics recorded by default (relative names resolve in the recorder's namespace).
DEFAULT_TOPICS: tuple[str, ...] = (
    "sensors/left", "sensors/right", "cmd_vel", "odom", "episode", "/clock",
)

#: Contract topics: type and the QoS their publishers (simulator, controller) offer.
CONTRACT_TOPICS: dict[str, tuple[str, QoSProfile]] = {
    "sensors/left": ("sensor_msgs/msg/Illuminance", SENSOR_QOS),
    "sensors/right": ("sensor_msgs/msg/Illuminance", SENSOR_QOS),
    "cmd_vel": ("geometry_msgs/msg/Twist", CMD_VEL_QOS),
    "odom": ("nav_msgs/msg/Odometry", ODOM_QOS),
    "episode": ("diagnostic_msgs/msg/DiagnosticArray", EPISODE_QOS),
    "/clock": ("rosgraph_msgs/msg/Clock", CLOCK_QOS),
}

#: Subscription queue depth: deep enough that a busy executor never drops a reliable
#: message, and that a late subscriber gets every latched episode start.
SUBSCRIPTION_DEPTH = 1000
#: Period of the graph check for topics that appear (or change QoS) later [s].
DISCOVERY_PERIOD = 0.1
#: The recorder's readiness report (private name: ``/<namespace>/<node name>/ready``).
READY_TOPIC = "~/ready"
#: Period of the check of the subscriptions' matched-publisher counts [s].
READY_PERIOD = 0.02

_COMPRESSIONS = ("zstd", "lz4", "none")
_INT64_MAX = 2**63 - 1
_NS = 1_000_000_000
_SCENARIO_ROOTS = frozenset(TYPED_SECTIONS) | {"vehicle"}
_SCENARIO_KEYS = frozenset(p.key for p in SCENARIO_PARAMS) | frozenset(
    p.key for p in RUNTIME_PARAMS
)


class RecorderError(ValueError):
    """A recorder parameter that cannot be used; the message names it."""


@dataclass
class _Topic:
    """One recorded topic: its subscription, bag handle and counter."""

    name: str  # fully qualified
    type_name: str | None = None
    qos: QoSProfile | None = None
    sub: Subscription | None = None
    handle: int | None = None
    bag_type: str | None = None
    stamped: bool = False
    count: int = 0


def _message_class(type_name: str) -> type:
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _has_header(msg_class: type) -> bool:
    fields = msg_class.get_fields_and_field_types()
    first = next(iter(fields.items()), (None, None))
    return first[1] == "std_msgs/Header"


def _header_stamp_ns(data: bytes) -> int | None:
    """``header.stamp`` [ns] of a CDR message whose first field is a std_msgs/Header."""
    if len(data) < 12:
        return None
    fmt = "<iI" if data[1] & 1 else ">iI"  # encapsulation 0x0001 = CDR little endian
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec * _NS + nsec


def adapt_qos(offered: Sequence[QoSProfile], depth: int = SUBSCRIPTION_DEPTH) -> QoSProfile:
    """Return a subscription profile compatible with every offered publisher profile.

    Reliable only if every publisher is reliable; transient local only if every publisher
    is (rosbag2's rule), keep last ``depth``.
    """
    reliable = bool(offered) and all(
        q.reliability == ReliabilityPolicy.RELIABLE for q in offered
    )
    latched = bool(offered) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _compatible(sub: QoSProfile, offered: Sequence[QoSProfile]) -> bool:
    """Whether a subscription with ``sub`` matches every offered profile."""
    for q in offered:
        if (sub.reliability == ReliabilityPolicy.RELIABLE
                and q.reliability != ReliabilityPolicy.RELIABLE):
            return False
        if (sub.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and q.durability != DurabilityPolicy.TRANSIENT_LOCAL):
            return False
    return True


def _contract_qos(profile: QoSProfile) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=SUBSCRIPTION_DEPTH,
        reliability=profile.reliability, durability=profile.durability,
    )


class RecorderNode(Node):
    """Record topics into a rosbag2-compatible MCAP bag without deserialising them.

    Parameters
    ----------
    node_name : str
        Default ``recorder``.
    output : str, optional
        Bag directory (parameter ``output``); must not exist.
    topics : sequence of str, optional
        Parameter ``topics`` (default :data:`DEFAULT_TOPICS`).
    compression : {"zstd", "lz4", "none"}, optional
        Parameter ``compression``.
    flush_interval : float, optional
        Parameter ``flush_interval`` [s].
    max_bag_size : int, optional
        Parameter ``max_bag_size`` [bytes], 0 = no split.
    max_bag_duration : float, optional
        Parameter ``max_bag_duration`` [s], 0 = no split.
    scenario_file : str, optional
        Parameter ``scenario_file``: its text is stored in the bag's custom_data.
    custom_data : mapping of str to str, optional
        Extra custom_data entries (e.g. from the runner).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).  Keyword arguments above win over overrides.

    Raises
    ------
    RecorderError
        For a missing ``output`` or a bad parameter value (naming it).
    BagExistsError
        If ``output`` exists (nothing is touched).
    ScenarioError
        If ``scenario_file`` is given but is not a valid scenario.

    Attributes
    ----------
    output : pathlib.Path
        The bag directory.
    scenario : Scenario or None
        The scenario found in the node's parameters (or ``scenario_file``).
    """

    def __init__(
        self,
        node_name: str = "recorder",
        *,
        output: str | Path | None = None,
        topics: Iterable[str] | None = None,
        compression: str | None = None,
        flush_interval: float | None = None,
        max_bag_size: int | None = None,
        max_bag_duration: float | None = None,
        scenario_file: str | Path | None = None,
        custom_data: dict[str, str] | None = None,
        **kwargs: Any,
    ) -> None:
        explicit = {
            "output": None if output is None else str(output),
            "topics": None if topics is None else [str(t) for t in topics],
            "compression": compression,
            "flush_interval": None if flush_interval is None else float(flush_interval),
            "max_bag_size": None if max_bag_size is None else int(max_bag_size),
            "max_bag_duration": None if max_bag_duration is None else float(max_bag_duration),
            "scenario_file": None if scenario_file is None else str(scenario_file),
        }
        overrides = list(kwargs.pop("parameter_overrides", None) or [])
        overrides += [Parameter(k, value=v) for k, v in explicit.items() if v is not None]
        super().__init__(node_name, parameter_overrides=overrides, **kwargs)
        self._writer: BagWriter | None = None
        self._timers: list[Any] = []
        self._declare()
        p = {name: self.get_parameter(name).value for name in (
            "output", "topics", "compression", "flush_interval", "max_bag_size",
            "max_bag_duration", "scenario_file")}
        if not p["output"]:
            raise RecorderError(
                "parameter 'output' is required: the bag directory to create "
                "(e.g. --ros-args -p output:=runs/bag1)"
            )
        if p["compression"] not in _COMPRESSIONS:
            raise RecorderError(
                f"parameter 'compression' = {p['compression']!r}: must be one of "
                + ", ".join(_COMPRESSIONS)
            )
        self.output = Path(p["output"])
        if self.output.exists() or self.output.is_symlink():
            raise BagExistsError(
                f"parameter 'output': {self.output} already exists; the recorder never "
                "overwrites a bag (choose a new directory name)"
            )
        names = list(p["topics"]) or list(DEFAULT_TOPICS)
        self.scenario, data = self._scenario_custom_data(p["scenario_file"])
        data.update(custom_data or {})
        self._topics: dict[str, _Topic] = {}
        for raw in names:
            name = self.resolve_topic_name(raw)
            if name not in self._topics:
                self._topics[name] = _Topic(name)
        data["recorded_topics"] = ",".join(self._topics)
        self._writer = BagWriter(
            self.output,
            compression=p["compression"],
            flush_interval_s=float(p["flush_interval"]),
            max_bag_size=int(p["max_bag_size"]) or None,
            max_bag_duration=float(p["max_bag_duration"]) or None,
            custom_data=data,
        )
        self._clock = self.get_clock()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        known = {self.resolve_topic_name(k): v for k, v in CONTRACT_TOPICS.items()}
        for t in self._topics.values():
            if t.name in known:
                type_name, qos = known[t.name]
                self._subscribe(t, type_name, _contract_qos(qos))
        self._pub_ready = self.create_publisher(DiagnosticArray, READY_TOPIC, STATUS_QOS)
        self._reported: dict[str, int] | None = None
        self._discover()
        self._report_matched()
        self._timers.append(
            self.create_timer(DISCOVERY_PERIOD, self._discover, clock=self._steady)
        )
        self._timers.append(
            self.create_timer(READY_PERIOD, self._report_matched, clock=self._steady)
        )
        fi = float(p["flush_interval"])
        self._timers.append(
            self.create_timer(min(max(fi / 2.0, 0.01), 1.0), self._flush, clock=self._steady)
        )
        self.get_logger().info(
            f"recording {', '.join(self._topics)} into {self.output} "
            f"({p['compression']}, flush every {fi:g} s)"
        )

    # ---- parameters ------------------------------------------------------------------
    def _declare(self) -> None:
        def d(name: str, kind: int, text: str, **kw: Any) -> ParameterDescriptor:
            return ParameterDescriptor(name=name, type=kind, description=text, read_only=True,
                                       **kw)

        self.declare_parameter("output", "", d(
            "output", ParameterType.PARAMETER_STRING,
            "bag directory to create (required; an existing path is refused)"))
        self.declare_parameter("topics", list(DEFAULT_TOPICS), d(
            "topics", ParameterType.PARAMETER_STRING_ARRAY,
            "topics to record; relative names resolve in the recorder's namespace"))
        self.declare_parameter("compression", "zstd", d(
            "compression", ParameterType.PARAMETER_STRING, "MCAP chunk compression",
            additional_constraints="one of " + ", ".join(_COMPRESSIONS)))
        self.declare_parameter("flush_interval", 1.0, d(
            "flush_interval", ParameterType.PARAMETER_DOUBLE,
            "finish and flush a chunk once it is this old: bounds the loss on a crash [s]",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0,
                                                     step=0.0)]))
        self.declare_parameter("max_bag_size", 0, d(
            "max_bag_size", ParameterType.PARAMETER_INTEGER,
            "split to a new file at this size, 0 = never [bytes]",
            integer_range=[IntegerRange(from_value=0, to_value=_INT64_MAX, step=0)]))
        self.declare_parameter("max_bag_duration", 0.0, d(
            "max_bag_duration", ParameterType.PARAMETER_DOUBLE,
            "split to a new file after this much log time, 0 = never [s]",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e9, step=0.0)]))
        self.declare_parameter("scenario_file", "", d(
            "scenario_file", ParameterType.PARAMETER_STRING,
            "scenario file whose text is stored in the bag's custom_data (optional)"))

    def _scenario_custom_data(self, scenario_file: str) -> tuple[Scenario | None, dict[str, str]]:
        """Return the scenario (this node's parameters or ``scenario_file``) and custom_data."""
        data = {"package_version": __version__, "recorder": self.get_fully_qualified_name()}
        given = _given_overrides(self)
        flat = {k: v for k, v in given.items()
                if k in _SCENARIO_KEYS or k.split(".")[0] in _SCENARIO_ROOTS}
        flat.pop("use_sim_time", None)
        scenario = None
        if flat:
            try:
                scenario = Scenario.from_flat(flat, f"node '{self.get_name()}' parameters")
            except ScenarioError as exc:
                self.get_logger().warning(f"no scenario recorded in custom_data: {exc}")
        if scenario_file:
            path = Path(scenario_file)
            try:
                data["scenario_file"] = path.read_text(encoding="utf-8")
            except OSError as exc:
                raise RecorderError(
                    f"parameter 'scenario_file': cannot read {path}: {exc}"
                ) from None
            data["scenario_file_path"] = str(path)
            if scenario is None:
                scenario = load_scenario(path)
        if scenario is not None:
            data["scenario"] = scenario.to_yaml()
            data["seed"] = str(scenario.seed)
        return scenario, data

    # ---- subscriptions ---------------------------------------------------------------
    def _subscribe(self, t: _Topic, type_name: str, qos: QoSProfile) -> None:
        if t.sub is not None:
            self.destroy_subscription(t.sub)
            t.sub = None
        try:
            cls = _message_class(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().error(
                f"cannot record {t.name}: message type {type_name!r} not importable ({exc})",
                throttle_duration_sec=10.0,
            )
            return
        t.type_name, t.qos, t.stamped = type_name, qos, _has_header(cls)
        t.sub = self.create_subscription(cls, t.name, self._callback(t), qos, raw=True)

    def _callback(self, t: _Topic):  # noqa: ANN202 - a closure for the hot path
        clock = self._clock
        stamp = _header_stamp_ns

        def on_message(data: bytes) -> None:
            writer = self._writer
            if writer is None or writer.closed:
                return
            log_ns = clock.now().nanoseconds
            pub_ns = stamp(data) if t.stamped else None
            if pub_ns is None:
                pub_ns = log_ns
            if t.handle is None and not self._add_to_bag(t):
                return
            writer.write(t.handle, data, log_ns, pub_ns)
            t.count += 1

        return on_message

    def _add_to_bag(self, t: _Topic) -> bool:
        """Declare ``t`` in the bag with the publishers' offered QoS; False if impossible."""
        if self._writer is None or self._writer.closed or t.type_name is None:
            return False
        if t.bag_type is not None and t.bag_type != t.type_name:
            return False  # type changed after recording started: warned in _discover
        infos = [i for i in self.get_publishers_info_by_topic(t.name)
                 if i.topic_type == t.type_name]
        t.handle = self._writer.add_topic(t.name, t.type_name, infos)
        t.bag_type = t.type_name
        return True

    def _discover(self) -> None:
        """Subscribe to topics that appeared; adapt subscriptions to the publishers."""
        for t in self._topics.values():
            infos = self.get_publishers_info_by_topic(t.name)
            if not infos:
                continue
            types = sorted({i.topic_type for i in infos})
            type_name = t.type_name if t.type_name in types else types[0]
            if len(types) > 1:
                self.get_logger().warning(
                    f"{t.name} has publishers of several types {types}: recording {type_name}",
                    throttle_duration_sec=10.0,
                )
            if t.bag_type is not None and type_name != t.bag_type:
                self.get_logger().warning(
                    f"{t.name} is now published as {type_name}, but was recorded as "
                    f"{t.bag_type}: its new messages are not recorded",
                    throttle_duration_sec=10.0,
                )
                continue
            offered = [i.qos_profile for i in infos if i.topic_type == type_name]
            if t.sub is None or t.type_name != type_name or not _compatible(t.qos, offered):
                if t.sub is not None:
                    self.get_logger().warning(
                        f"re-subscribing {t.name} [{type_name}] with a QoS compatible with "
                        "its publishers"
                    )
                self._subscribe(t, type_name, adapt_qos(offered))
            if t.handle is None and t.sub is not None:
                self._add_to_bag(t)

    def _report_matched(self) -> None:
        """Publish the matched-publisher counts on ``~/ready`` when they changed."""
        matched = self.matched_publishers()
        if matched == self._reported:
            return
        self._reported = matched
        name = self.get_fully_qualified_name()
        ok = all(n > 0 for n in matched.values())
        msg = DiagnosticArray()
        msg.header.stamp = self._steady.now().to_msg()
        msg.status = [DiagnosticStatus(
            level=DiagnosticStatus.OK if ok else DiagnosticStatus.WARN,
            name=f"{name}: ready", hardware_id=name,
            message="every topic matched" if ok else "waiting for publishers",
            values=[KeyValue(key=k, value=str(v)) for k, v in matched.items()],
        )]
        self._pub_ready.publish(msg)

    def _flush(self) -> None:
        if self._writer is not None and not self._writer.closed:
            self._writer.flush_if_due()

    # ---- public API ------------------------------------------------------------------
    @property
    def topics(self) -> list[str]:
        """Fully qualified names of the topics being recorded."""
        return list(self._topics)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return {name: t.count for name, t in self._topics.items()}

    def ready(self) -> bool:
        """Whether every topic is subscribed and matched with every publisher in the graph.

        Contract topics are subscribed at construction, so before a simulator exists this
        is already True; spin until it holds again after starting publishers elsewhere to
        be sure that nothing they publish is missed.
        """
        for t in self._topics.values():
            if t.sub is None:
                return False
            n_pub = sum(1 for i in self.get_publishers_info_by_topic(t.name)
                        if i.topic_type == t.type_name)
            if t.sub.get_publisher_count() < n_pub:
                return False
        return True

    def matched_publishers(self) -> dict[str, int]:
        """Per topic, the publishers this recorder's subscription is matched with.

        The recorder's own side of discovery, also reported on ``~/ready``.
        """
        return {name: t.sub.get_publisher_count() if t.sub is not None else 0
                for name, t in self._topics.items()}

    def received_all(self, published: Mapping[str, int]) -> bool:
        """Whether every recorded topic in ``published`` (name -> count) has been written.

        The end-of-run protocol of :func:`~braitenberg_ros.nodes.runner.run`, which spins
        until this holds (bounded) before it tears the nodes down.
        """
        counts = self.counts
        return all(counts[k] >= n for k, n in published.items() if k in counts)

    def drain(
        self, expected: Mapping[str, int] | None = None, *, timeout: float = 2.0,
        idle: float = 0.2,
    ) -> bool:
        """Take the messages still queued for the recorder after its executor stopped.

        :func:`~braitenberg_ros.nodes.runner.run` already waits for :meth:`received_all`;
        this is for other set-ups (the node must not be on a spinning executor).

        Parameters
        ----------
        expected : mapping of str to int, optional
            Topic (fully qualified) -> number of messages published.  Spin until every
            count is reached.  Without it, spin until no message arrived for ``idle``.
        timeout : float
            Give up after this many seconds [s].
        idle : float
            Quiet period that ends the drain when ``expected`` is not given [s].

        Returns
        -------
        bool
            Whether the expected counts were reached (without ``expected``: True).
        """
        ex = SingleThreadedExecutor(context=self.context)
        ex.add_node(self)
        deadline = time.monotonic() + timeout
        try:
            last_total, quiet_since = sum(self.counts.values()), time.monotonic()
            while True:
                now = time.monotonic()
                if expected is not None:
                    if all(self.counts.get(k, 0) >= n for k, n in expected.items()):
                        return True
                elif now - quiet_since >= idle:
                    return True
                if now >= deadline:
                    return expected is None
                ex.spin_once(timeout_sec=min(0.02, deadline - now))
                total = sum(self.counts.values())
                if total != last_total:
                    last_total, quiet_since = total, time.monotonic()
        finally:
            ex.remove_node(self)
            ex.shutdown()

    def close(self, custom_data: Mapping[str, str] | None = None) -> dict[str, int]:
        """Finish the bag (summary, footer, metadata.yaml); return the counts per topic.

        Parameters
        ----------
        custom_data : mapping of str to str, optional
            Entries added to the bag's custom_data (e.g. run statistics).

        Idempotent; messages arriving afterwards are ignored.
        """
        writer = self._writer
        if writer is not None and not writer.closed:
            for timer in self._timers:
                timer.cancel()
            try:
                writer.update_custom_data({**(custom_data or {}), "message_counts": ",".join(
                    f"{k}={v}" for k, v in self.counts.items())})
            finally:
                writer.close()
            # after a signal the context is shut down: log without the /rosout publisher
            logger = (self.get_logger() if self.context.ok()
                      else rclpy.logging.get_logger(self.get_name()))
            logger.info(
                f"closed {self.output}: " + ", ".join(f"{k} {v}" for k, v in self.counts.items())
            )
        return self.counts

    def destroy_node(self) -> None:
        """Finish the bag, then destroy the node."""
        self.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run braitenberg_ros recorder --ros-args -p output:=BAG [...]``.

    Returns 0 after a clean stop (SIGINT or SIGTERM: rclpy's handlers shut the context
    down, the spin ends and ``destroy_node`` finishes the bag), 1 for bad parameters or an
    existing output (logged on stderr, nothing touched).
    """
    return spin_node(RecorderNode, args, name="recorder",
                     errors=(RecorderError, BagError, ScenarioError))


if __name__ == "__main__":
    sys.exit(main())
