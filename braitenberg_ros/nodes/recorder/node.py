# SPDX-License-Identifier: Apache-2.0
"""The recorder node: the contract topics of one or more robots -> one MCAP bag.

``ros2 run braitenberg_ros recorder --ros-args -p output:=runs/bag1 [--params-file SCENARIO]``

Raw subscriptions (:mod:`.recorder_topics`) hand the CDR bytes of the contract topics (in
the node's namespace or each of ``namespaces``) and ``/clock`` to the bag unchanged.
Parameters are declared through :mod:`..params` (docs/ros.md, "Recorder parameters"); a shared
scenario file is validated once, as a whole, and stored in custom_data.  ``use_sim_time``
defaults to true: ``log_time`` is the recorder's sim time when it takes a message, the
last ``/clock`` taken (in queue order with the other topics) or the newest header stamp
taken if that is later, so that no message is logged before its stamp (custom_data
``log_time_clock``).  custom_data ``episodes`` lists the
complete and partial episodes (:mod:`.recorded_episodes`); with ``episodes`` N > 0 the
bag is finished after N complete ones.  ``~/ready`` (:mod:`.readiness`) says when every
contract topic is matched.  SIGINT/SIGTERM finish the bag with what was delivered;
SIGKILL loses at most about ``flush_interval`` (``braitenberg recover``).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from rclpy.time import Time
from std_msgs.msg import String

from ... import __version__
from ...bags import BagError, BagExistsError, BagWriter
from ...bags.cdr import header_stamp_ns
from ...model.contract import (
    CLOCK,
    EPISODE,
    SCENARIO,
    TOPIC_TYPES,
    EpisodeStart,
    EpisodeVerdict,
    MessageError,
)
from ...model.scenario import Scenario, ScenarioError, load_scenario
from ..params import (
    RECORDER_PARAMS,
    given_overrides,
)
from ..protocol.readiness import READY_TOPIC, ReadinessReporter
from ..qos import STEP_DEPTH
from ..scenario_params import ScenarioParameters
from ..spin import spin_node
from .completeness import EpisodeFollower
from .end_of_run import drain, received_all
from .subscriptions import (
    CONTRACT_TOPICS,
    VIEW_TOPICS,
    RecordedTopic,
    RecordedTopics,
    expand_names,
)

__all__ = [
    "CONTRACT_TOPICS",
    "DEFAULT_TOPICS",
    "READY_TOPIC",
    "RecorderError",
    "RecorderNode",
    "main",
]

#: Topics recorded by default (relative names resolve in each recorded namespace): the
#: contract and the robot for viewers (/tf, /tf_static where tf2_msgs imports).
DEFAULT_TOPICS: tuple[str, ...] = (*CONTRACT_TOPICS, *VIEW_TOPICS)
#: Periods of the graph check and of the matched-publisher check [s].
DISCOVERY_PERIOD, READY_PERIOD = 0.1, 0.02
#: Wall time the recorder keeps taking messages after its last episode completed [s]
#: (the controller's answer to the last sensors may be taken after the last odom).
FINISH_GRACE = 0.25
#: Longest wait on a stop for messages already delivered to this process [s].
STOP_GRACE = 0.5
#: With ``episodes`` N: once a simulator that runs at least N episodes has ended all of
#: them (their verdicts are taken) while fewer than N are whole, and either later stamps
#: show that what is missing will not come or no message has come for this long [s], the
#: bag is finished with what was delivered and the recorder exits with status 1
#: (:attr:`RecorderNode.lost`).  A simulator running until stopped is waited for.
LOSS_GRACE = 2.0
#: Period of the check for episodes that can no longer complete [s].
WATCH_PERIOD = 0.25
#: What a message means to the recorder besides being written (``RecorderNode._kind``):
#: nothing, the ``/clock`` of the log times, an odom or sensor stamp, an episode start
#: or verdict, a simulator's scenario.
_PLAIN, _CLOCK, _STAMP, _EPISODE_MESSAGE, _SCENARIO = range(5)


class RecorderError(ValueError):
    """A recorder parameter that cannot be used; the message names it."""


class RecorderNode(Node):
    """Record topics into a rosbag2-compatible MCAP bag without deserialising them.

    Parameters
    ----------
    node_name : str
        Default ``recorder``.
    output, topics, namespaces, compression, flush_interval, max_bag_size, \
max_bag_duration, scenario_file, episodes : optional
        The parameters of the same names (module docstring); given here they win over
        ``parameter_overrides``.
    custom_data : mapping of str to str, optional
        Extra custom_data entries (e.g. from the runner).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).

    Raises
    ------
    RecorderError, ScenarioError, BagExistsError
        A missing ``output``; a bad value or scenario (naming the key); an existing
        ``output`` (nothing is touched).

    Attributes
    ----------
    output : pathlib.Path
        The bag directory.
    scenario : Scenario or None
        The scenario found in the node's parameters (or ``scenario_file``).
    finished : rclpy.task.Future
        Done once the bag is closed after ``episodes`` complete episodes (or, with fewer
        whole, once the simulators ended them and nothing more came: see :attr:`lost`).
    lost : list of str
        One line per episode that cannot be recorded whole ("<ns>episode i: what is
        missing"), logged as a warning when found: its messages were lost (the recorder
        fell more than the writers' history behind them) or sent before it was there.
    """

    def __init__(
        self,
        node_name: str = "recorder",
        *,
        output: str | Path | None = None,
        topics: Iterable[str] | None = None,
        namespaces: Iterable[str] | None = None,
        compression: str | None = None,
        flush_interval: float | None = None,
        max_bag_size: int | None = None,
        max_bag_duration: float | None = None,
        scenario_file: str | Path | None = None,
        episodes: int | None = None,
        custom_data: Mapping[str, str] | None = None,
        **kwargs: Any,
    ) -> None:
        explicit = {
            "output": output,
            "topics": topics,
            "namespaces": namespaces,
            "compression": compression,
            "flush_interval": flush_interval,
            "max_bag_size": max_bag_size,
            "max_bag_duration": max_bag_duration,
            "scenario_file": scenario_file,
            "episodes": episodes,
        }
        overrides = list(kwargs.pop("parameter_overrides", None) or [])
        overrides += [Parameter(k, value=_plain(v)) for k, v in explicit.items() if v is not None]
        super().__init__(node_name, parameter_overrides=overrides, **kwargs)
        self._writer: BagWriter | None = None
        self._own_timers: list[Any] = []  # not Node._timers, which rclpy keeps itself
        self.finished: Future = Future()
        self.lost: list[str] = []
        self._gave_up: RecorderError | None = None
        self._idle = (-1, 0)  # (messages written, steady time [ns] since which no more came)
        self._stop_requested = False
        try:
            self._configure(custom_data)
        except BaseException:
            super().destroy_node()  # a refused start leaves no node (nor rosout logger) behind
            raise

    def _configure(self, custom_data: Mapping[str, str] | None) -> None:
        given = given_overrides(self)
        if "use_sim_time" not in given:  # the package's runs are stamped in sim time
            self.set_parameters([Parameter("use_sim_time", value=True)])
        params = ScenarioParameters(
            self,
            (),
            own=RECORDER_PARAMS,
            sections=(),
            scenario="optional",
            string_lists={
                "topics": (
                    list(DEFAULT_TOPICS),
                    "topics to record; relative names resolve in each of 'namespaces'",
                ),
                "namespaces": (
                    [],
                    "namespaces of the robots to record (default: the recorder's own)",
                ),
            },
        )
        p, names, spaces = (
            params.own_values,
            params.string_lists["topics"],
            params.string_lists["namespaces"],
        )
        if not p["output"]:
            raise RecorderError(
                "parameter 'output' is required: the bag directory to create "
                "(e.g. --ros-args -p output:=runs/bag1)"
            )
        self.output = Path(p["output"])
        if self.output.exists() or self.output.is_symlink():
            raise BagExistsError(
                f"parameter 'output': {self.output} already exists; the recorder never "
                "overwrites a bag (choose a new directory name)"
            )
        self.scenario = params.scenario
        data = self._custom_data(p["scenario_file"])
        data.update(custom_data or {})
        self._quota = int(p["episodes"])
        self._ran: dict[str, Scenario] = {}  # namespace -> scenario its simulator runs
        self._sim_time = bool(self.get_parameter("use_sim_time").value)

        self._handles: dict[str, int] = {}
        # per topic in the bag: (handle, kind), what _on_message does with its messages
        self._routes: dict[str, tuple[int, int]] = {}
        self._topics = RecordedTopics(self, expand_names(names, spaces), self._on_message)
        self._counts: dict[str, int] = dict.fromkeys(self._topics.topics, 0)
        self._episodes = EpisodeFollower(self._topics.topics)
        data["recorded_topics"] = ",".join(self._topics.topics)
        self._writer = BagWriter(
            self.output,
            compression=p["compression"],
            flush_interval_s=float(p["flush_interval"]),
            max_bag_size=int(p["max_bag_size"]) or None,
            max_bag_duration=float(p["max_bag_duration"]) or None,
            custom_data=data,
            clock="sim" if self._sim_time else "system",
            # a new chunk at every episode: a crash loses only the episode in progress
            flush_before=[t for t in self._topics.topics if t.rsplit("/", 1)[-1] == EPISODE],
        )
        self._clock = self.get_clock()
        self._clock_ns: int | None = None  # sim time of the last /clock taken
        if self._sim_time and CLOCK in self._topics.topics:
            self._drop_time_source_subscription()
        self._log_ns = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._ready = ReadinessReporter(self)
        self._graph_ok = False
        self._finish_timer: Any = None
        self._discover()
        self._report()
        fi = float(p["flush_interval"])
        for period, callback in (
            (DISCOVERY_PERIOD, self._discover),
            (READY_PERIOD, self._report),
            (min(max(fi / 2.0, 0.01), 1.0), self._flush),
            (WATCH_PERIOD, self._watch),
        ):
            self._own_timers.append(self.create_timer(period, callback, clock=self._steady))
        self.get_logger().info(
            f"recording {', '.join(self._topics.topics)} into {self.output} ({p['compression']}"
            f", flush every {fi:g} s, log time from {'/clock' if self._sim_time else 'system'}"
            f", episodes {self._quota or 'until stopped'})"
        )

    # ---- parameters ------------------------------------------------------------------
    def _custom_data(self, scenario_file: str) -> dict[str, str]:
        data = {"package_version": __version__, "recorder": self.get_fully_qualified_name()}
        if scenario_file:
            path = Path(scenario_file)
            try:
                data["scenario_file"] = path.read_text(encoding="utf-8")
            except OSError as exc:
                raise RecorderError(
                    f"parameter 'scenario_file': cannot read {path}: {exc}"
                ) from None
            data["scenario_file_path"] = str(path)
            if self.scenario is None:
                self.scenario = load_scenario(path)
        if self.scenario is not None:
            data["scenario"] = self.scenario.to_yaml()
            data["seed"] = str(self.scenario.seed)
        return data

    # ---- messages ----------------------------------------------------------------------
    def _on_message(self, t: RecordedTopic, data: bytes, stamp: int | None) -> None:
        route = self._routes.get(t.name)
        if route is None:
            route = self._route(t)
            if route is None:
                return
        handle, kind = route
        if kind == _CLOCK:  # in queue order with the other topics
            self._clock_ns = header_stamp_ns(data)
        log_ns = self._clock_ns
        if log_ns is None:
            log_ns = self._clock.now().nanoseconds
        if self._sim_time and stamp is not None and stamp > log_ns:
            log_ns = stamp  # a message stamped t: sim time is >= t
        if log_ns < self._log_ns:  # the node clock may run ahead
            log_ns = self._log_ns
        else:
            self._log_ns = log_ns
        self._writer.write(handle, data, log_ns, log_ns if stamp is None else stamp)
        self._counts[t.name] += 1
        if kind == _STAMP:
            if stamp is not None and self._episodes.stamp(t.name, stamp):
                self._completed()
        elif kind == _EPISODE_MESSAGE:
            if self._track_episode_message(t.name, data):
                self._completed()
        elif kind == _SCENARIO:
            self._take_scenario(t.name, data)

    def _route(self, t: RecordedTopic) -> tuple[int, int] | None:
        """Add ``t`` to the bag if it is not yet; return its (handle, kind) or None."""
        if not self._recording():
            return None
        if t.name not in self._handles and self._add_to_bag(t) is None:
            return None
        return self._routes.get(t.name)

    def _kind(self, t: RecordedTopic) -> int:
        """Return what a message on ``t`` means to the recorder besides being written."""
        if t.name == CLOCK and self._sim_time:
            return _CLOCK
        if self._episodes.follows(t.name):
            episodes = self._episodes
            if episodes.is_episode_topic(t.name) or episodes.is_verdict_topic(t.name):
                return _EPISODE_MESSAGE
            return _STAMP
        if t.name.endswith("/" + SCENARIO) and t.type_name == TOPIC_TYPES[SCENARIO]:
            return _SCENARIO
        return _PLAIN

    def _completed(self) -> None:
        """Finish the bag soon if the quota of complete episodes is reached (one completed)."""
        if self._quota and self._finish_timer is None and self._episodes.all_have(self._quota):
            self._finish_timer = self.create_timer(FINISH_GRACE, self._finish, clock=self._steady)

    def _track_episode_message(self, topic: str, data: bytes) -> bool:
        """Follow an episode start or verdict; return whether it completed an episode."""
        msg = deserialize_message(data, DiagnosticArray)
        values = {kv.key: kv.value for s in msg.status for kv in s.values}
        try:
            if self._episodes.is_verdict_topic(topic):
                verdict = EpisodeVerdict.from_values(values, f"{topic} message")
                if not verdict.reproducible:
                    self.get_logger().warning(
                        f"{topic}: episode {verdict.index} {verdict.describe()}: recorded as such"
                    )
                return self._episodes.verdict(topic, verdict)
            t0 = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            start = EpisodeStart.from_values(values, f"{topic} message")
            return self._episodes.episode(
                topic, start.index, t0, start.n_steps, start.step, start.episodes
            )
        except (MessageError, ValueError) as exc:
            self.get_logger().warning(
                f"{topic}: message not understood ({exc}): its episode is not followed"
            )
            return False

    def _take_scenario(self, topic: str, data: bytes) -> None:
        """Store the scenario a simulator says it runs (``scenario``, latched)."""
        text = deserialize_message(data, String).data
        ns = topic[: -len(SCENARIO)]
        try:
            ran = Scenario.from_yaml_text(text, f"{topic} message")
        except ScenarioError as exc:
            self.get_logger().error(f"{topic}: not a scenario ({exc}); not stored")
            return
        if ns in self._ran and self._ran[ns].params == ran.params:
            return
        self._ran[ns] = ran
        if self.scenario is not None and ran.params != self.scenario.params:
            self.get_logger().warning(
                f"the simulator in {ns} runs another scenario than this recorder was given "
                f"({self._scenario_diff(ran)}): the bag stores the simulator's"
            )
        elif self.scenario is None:
            self.get_logger().info(f"scenario of {ns} taken from {topic}")

    def _scenario_diff(self, ran: Scenario) -> str:
        mine, theirs = self.scenario.params, ran.params
        keys = [k for k in sorted(set(mine) | set(theirs)) if mine.get(k) != theirs.get(k)]
        return ", ".join(f"{k}: {mine.get(k)!r} given, {theirs.get(k)!r} run" for k in keys[:4])

    def _ran_custom_data(self) -> dict[str, str]:
        """custom_data entries for the scenarios the simulators said they run."""
        if not self._ran:
            return {}
        scenarios = list(self._ran.values())
        first = scenarios[0]
        data = {
            "scenario": first.to_yaml(),
            "seed": str(first.seed),
            "scenario_source": "published by the simulator",
        }
        for ns, scn in self._ran.items():
            if scn.params != first.params:
                data[f"scenario {ns}"] = scn.to_yaml()
        return data

    def _finish(self) -> None:
        """Finish the bag: ``episodes`` complete episodes are recorded."""
        self._finish_timer.cancel()
        self.close()
        if not self.finished.done():
            self.finished.set_result(self.episodes_recorded())

    def _add_to_bag(self, t: RecordedTopic) -> int | None:
        """Declare ``t`` in the bag with the publishers' offered QoS."""
        if not self._recording() or t.type_name is None:
            return None
        handle = self._writer.add_topic(t.name, t.type_name, self._topics.publishers(t))
        self._handles[t.name] = handle
        self._routes[t.name] = (handle, self._kind(t))
        return handle

    def _recorded_type(self, name: str) -> str | None:
        return self._topics.topics[name].type_name if name in self._handles else None

    def _discover(self) -> None:
        self._topics.discover(self._recorded_type)
        for t in self._topics.topics.values():
            if t.name not in self._handles and t.sub is not None and self._topics.publishers(t):
                self._add_to_bag(t)
        self._graph_ok = self._topics.all_matched()

    def _drop_time_source_subscription(self) -> None:
        """Destroy rclpy's own ``/clock`` subscription (its TimeSource's, for sim time).

        The recorder takes ``/clock`` itself, raw and in queue order with the other topics
        (``_on_message``); the TimeSource's second subscription deserialised every tick
        into a Python callback (about a tenth of the recorder's cost per lockstep step)
        only to set the node clock, which :meth:`_sync_clock` sets from the ticks taken.
        """
        ours = {t.sub for t in self._topics.topics.values()}
        for sub in list(self.subscriptions):
            if sub.topic_name == CLOCK and not sub.raw and sub not in ours:
                self.destroy_subscription(sub)

    def _sync_clock(self) -> None:
        """Set the node clock (sim time) to the last ``/clock`` taken (timers, not per tick)."""
        if self._sim_time and self._clock_ns is not None:
            self._clock.set_ros_time_override(
                Time(nanoseconds=self._clock_ns, clock_type=ClockType.ROS_TIME)
            )

    def _report(self) -> None:
        """Publish ``~/ready``: every required contract topic and every publisher matched."""
        self._sync_clock()
        if self._recording():
            matched = self.matched_publishers()
            contract = [t.name for t in self._topics.topics.values() if t.required]
            self._ready.update(self._graph_ok and all(matched[n] > 0 for n in contract), matched)

    def _flush(self) -> None:
        if self._recording():
            self._writer.flush_if_due()

    def _watch(self) -> None:
        """Name episodes that can no longer complete; give up once nothing more can come."""
        if not self._recording():
            return
        for ns, index, why in self._episodes.newly_overtaken():
            line = f"episode {index} of {ns}: {why}"
            self.lost.append(line)
            self.get_logger().warning(
                f"{line}: it will not be in the bag whole (the recorder fell more than "
                f"the writers' history of {STEP_DEPTH} messages behind them, or started "
                "after they were sent); the analysis leaves it out"
            )
        quota = self._quota
        if not quota or self._finish_timer is not None:
            return
        short, sure = self._episodes.short_of(quota)
        if not short:
            return
        if sure:  # later stamps show that what is missing will not come
            self._give_up(quota)
            return
        total, now = sum(self._counts.values()), self._steady.now().nanoseconds
        if total != self._idle[0]:
            self._idle = (total, now)
        elif now - self._idle[1] >= LOSS_GRACE * 1e9:  # the last episode: nothing comes
            self._give_up(quota)

    def _give_up(self, quota: int) -> None:
        """Finish the bag: the simulators ended ``quota`` episodes, fewer are whole."""
        summary = self._episodes.summary()
        self._gave_up = RecorderError(
            f"the simulator(s) ended the {quota} or more episode(s) they run but fewer "
            "are recorded whole "
            f"({summary}) and what is missing is not coming: {self.output} is finished "
            "with what was delivered"
            + (f"; the {len(self.lost)} with lost messages are named above" if self.lost else "")
        )
        self.get_logger().error(str(self._gave_up))
        self._finish_timer = self.create_timer(0.0, self._finish, clock=self._steady)

    def failure(self) -> RecorderError | None:
        """Why the recorder gave up on its ``episodes`` (messages lost), else None."""
        return self._gave_up if self.finished.done() else None

    # ---- public API ------------------------------------------------------------------
    @property
    def quota(self) -> int:
        """Complete episodes after which the bag is finished (0 = until stopped)."""
        return self._quota

    @property
    def topics(self) -> list[str]:
        """Fully qualified names of the topics being recorded."""
        return list(self._topics.topics)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return dict(self._counts)

    def ready(self) -> bool:
        """Whether every topic is subscribed and matched with every publisher in the graph."""
        return self._topics.all_matched()

    def matched_publishers(self) -> dict[str, int]:
        """Per topic, the publishers this recorder's subscription is matched with."""
        return self._topics.matched()

    def episodes_recorded(self) -> dict[str, dict[str, list[int]]]:
        """Per recorded namespace: the ``complete`` and ``partial`` episode indices."""
        return self._episodes.summary()

    def received_all(self, published: Mapping[str, int]) -> bool:
        """Whether every recorded topic in ``published`` (name -> count) has been written."""
        return received_all(self._counts, published)

    def drain(
        self, expected: Mapping[str, int] | None = None, *, timeout: float = 2.0, idle: float = 0.2
    ) -> bool:
        """Take the messages still queued after the executor stopped (:func:`.drain`)."""
        return drain(self, lambda: self._counts, expected, timeout=timeout, idle=idle)

    def close(self, custom_data: Mapping[str, str] | None = None) -> dict[str, int]:
        """Finish the bag, adding ``custom_data``; return the counts per topic (idempotent)."""
        writer = self._writer
        if writer is None or writer.closed:
            return self.counts
        for timer in self._own_timers:
            timer.cancel()
        self._routes = {}  # later messages find no route: _add_to_bag refuses them
        episodes = self.episodes_recorded()
        try:
            writer.update_custom_data(
                {
                    **self._ran_custom_data(),
                    **(custom_data or {}),
                    "message_counts": ",".join(f"{k}={v}" for k, v in self._counts.items()),
                    "episodes": json.dumps(episodes, sort_keys=True),
                    "episode_verdicts": json.dumps(self._episodes.verdicts(), sort_keys=True),
                }
            )
        finally:
            writer.close()
        ok = self.context.ok()
        if ok:  # tell whoever waits for this recorder that it no longer records
            self._ready.update(False, dict.fromkeys(self._counts, 0))
        # after a signal the context is shut down: a logger the /rosout publisher of this
        # node does not serve (the node's own name would fail to publish and say so)
        logger = self.get_logger() if ok else rclpy.logging.get_logger(f"{self.get_name()}.bag")
        partial = any(e["partial"] for e in episodes.values())
        (logger.warning if partial else logger.info)(
            f"closed {self.output}: {self._counts}; episodes {episodes}"
        )
        return self.counts

    def request_stop(self) -> None:
        """End the recording (the executable's SIGINT/SIGTERM): see :meth:`destroy_node`."""
        self._stop_requested = True
        if not self.finished.done():
            self.finished.set_result(self.episodes_recorded())

    def finish(self) -> None:
        """Finish the bag (after a stop request, with what was delivered: ``STOP_GRACE``)."""
        if self._stop_requested and self.context.ok() and self._recording():
            self.drain(timeout=STOP_GRACE, idle=0.1)
        self.close()

    def destroy_node(self) -> None:
        """Finish the bag (:meth:`finish`), then destroy the node."""
        self.finish()
        super().destroy_node()

    def _recording(self) -> bool:
        return self._writer is not None and not self._writer.closed


def _plain(value: Any) -> Any:
    """Convert a keyword argument to a parameter value (paths: str, iterables: lists)."""
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, list | tuple | set) or hasattr(value, "__next__"):
        return [str(v) for v in value]
    return value


def main(args: list[str] | None = None) -> int:
    """``ros2 run braitenberg_ros recorder --ros-args -p output:=BAG [...]``.

    Returns 0 after a clean stop (SIGINT or SIGTERM, or ``episodes`` complete episodes
    recorded), 1 for bad parameters or an existing output (logged, nothing touched), and 1
    when the simulators ended ``episodes`` episodes of which fewer reached the bag whole
    (messages lost; the bag holds what was delivered, :data:`LOSS_GRACE`).
    """
    # a stop request completes ``finished``; destroy_node then drains what was delivered
    return spin_node(
        RecorderNode,
        args,
        name="recorder",
        errors=(RecorderError, BagError, ScenarioError),
        until=lambda node: node.finished,
        on_stop=lambda node: node.request_stop(),
        finish=lambda node: node.finish(),
        failure=lambda node: node.failure(),
    )


if __name__ == "__main__":
    sys.exit(main())
