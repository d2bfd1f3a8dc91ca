# SPDX-License-Identifier: Apache-2.0
"""The controller node: vehicle 3a's ipsilateral, decreasing connections.

Subscribes ``sensors/left`` and ``sensors/right`` (sensor_msgs/msg/Illuminance), pairs the
readings by ``header.stamp`` and answers each pair twice: on ``cmd_vel_stamped``
(geometry_msgs/msg/TwistStamped, header.stamp = the pair's stamp, frame ``base_link`` with
the ``frame_prefix``, :mod:`.frames`),
which the lockstep simulator pairs exactly, and on ``cmd_vel`` (geometry_msgs/msg/Twist,
the contract topic for realtime, recorders and outside drivers)::

    v_r = F(s_r),  v_l = F(s_l),
    v = (v_r + v_l) / 2  [m/s],   omega = (v_r - v_l) / d  [rad/s]

(:func:`braitenberg_ros.model.dynamics.wheel_twist`, evaluated on floats by
:class:`~braitenberg_ros.model.dynamics.ScalarModel`, equal to it to the bit).  F is the
scenario's connection: ``connection.type`` is read-only; its coefficients
(``connection.a0``, ``connection.a1``, ``connection.scale``) may change at run time, and a
change that would make F non-decreasing (F' >= 0, e.g. ``a1 <= 0``) is rejected with a
reason.

Robustness: a pair with a non-finite reading produces no command (throttled warning,
counter ``non_finite``).  A reading whose partner has not arrived within ``pair_timeout``
[s] (checked by a steady-clock timer) is dropped, counted in ``unpaired_dropped`` and
reported in the log.  The controller needs no clock of its own; it answers every complete
pair, whatever its stamp.  Two readings for one side with one stamp (a second sensor
publisher reusing the stamps) leave that stamp unanswered; while the sensor topics have
more than one publisher no reading is used at all.  A pair that forms again for a stamp
already answered is answered again, so the simulator sees the disagreement (a conflict).
It declares only the ``connection.*`` and ``vehicle.*`` keys
(and ``pair_timeout``), but checks the whole scenario file.

Readiness: ``~/ready`` (diagnostic_msgs/msg/DiagnosticArray, latched,
:mod:`.readiness`) says ``ready = true`` once both sensor subscriptions are matched with a
publisher and a command publisher with a subscription: its own side of DDS discovery,
which the lockstep simulator waits for before the first pair (:mod:`.start_gate`).
"""

from __future__ import annotations

import collections
import math
import sys
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.constants import S_TO_NS
from rclpy.node import Node
from sensor_msgs.msg import Illuminance

from ..bags.cdr import CdrError, CdrTemplate, stamped_doubles
from ..model import contract as topic
from ..model.dynamics import ScalarModel
from ..model.scenario import Scenario, ScenarioError
from .frames import declare_frames
from .protocol.readiness import ReadinessReporter
from .qos import CMD_VEL_QOS, SENSOR_QOS
from .scenario_params import ScenarioParameters
from .spin import Guard, spin_node
from .timing import timer_period

__all__ = ["ControllerNode", "check_decreasing", "main"]

#: Stimulus levels at which F' < 0 is checked (the schema's ranges already imply it for
#: the built-in connections; this guards any connection type added later).
_PROBE = np.linspace(-10.0, 10.0, 81)


def check_decreasing(scenario: Scenario, runtime: Mapping[str, Any] | None = None) -> str | None:
    """Reason why the scenario's F is not decreasing (vehicle 3a needs F' < 0), or None."""
    conn = scenario.connection
    dF = np.asarray(conn.dF(_PROBE), dtype=float)
    bad = ~(dF < 0.0)
    if bad.any():
        s = float(_PROBE[np.argmax(bad)])
        return (
            f"connection {conn!r} is not decreasing: F'({s:g}) = {float(dF[np.argmax(bad)]):g}"
            " >= 0; vehicle 3a needs F' < 0 (e.g. linear a1 > 0)"
        )
    return None


class ControllerNode(Node):
    """Vehicle 3a controller: pairs sensor readings by stamp and publishes the twist.

    Parameters
    ----------
    node_name : str
        Default ``controller``.
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).

    Attributes
    ----------
    commands : int
        Twists published.
    unpaired_dropped : int
        Readings dropped because their partner did not arrive within ``pair_timeout``.
    non_finite : int
        Pairs with a non-finite reading (no command sent).
    duplicates, withheld : int
        Readings dropped as duplicates of a waiting stamp, or because several nodes
        publish the sensor topics.
    """

    def __init__(self, node_name: str = "controller", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._guard = Guard()
        self._p = ScenarioParameters(
            self,
            ("pair_timeout",),
            check=check_decreasing,
            on_change=self._on_params,
            sections=("connection.", "vehicle."),
            node_keys=("scenario_file",),
        )
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.commands = 0
        self.unpaired_dropped = 0
        self.non_finite = 0
        self.duplicates = 0
        self.withheld = 0
        self._poisoned: collections.deque[int] = collections.deque(maxlen=256)
        self._answered: collections.deque[int] = collections.deque(maxlen=16)
        # stamp [ns] -> (reading, steady arrival time [ns]) of readings awaiting a partner
        self._left: dict[int, tuple[float, int]] = {}
        self._right: dict[int, tuple[float, int]] = {}
        # serialised once; only v and omega are rewritten per command (see bags.cdr)
        self._cdr = CdrTemplate(Twist(), {"v": ("linear.x", "d"), "w": ("angular.z", "d")})
        self._set_v, self._set_w = self._cdr.setter("v"), self._cdr.setter("w")
        stamped = TwistStamped()
        stamped.header.frame_id = declare_frames(self).base_link
        self._cdr_st = CdrTemplate(
            stamped,
            {
                "sec": ("header.stamp.sec", "i"),
                "nsec": ("header.stamp.nanosec", "I"),
                "v": ("twist.linear.x", "d"),
                "w": ("twist.angular.z", "d"),
            },
        )
        self._set_st = [self._cdr_st.setter(f) for f in ("sec", "nsec", "v", "w")]
        self._pub = self.create_publisher(Twist, topic.CMD_VEL, CMD_VEL_QOS)
        self._pub_st = self.create_publisher(TwistStamped, topic.CMD_VEL_STAMPED, CMD_VEL_QOS)
        g = self._guard
        # raw: the stamp and the reading are read from the CDR bytes (no message objects)
        self._sub_l = self.create_subscription(
            Illuminance, topic.SENSOR_LEFT, g(self._on_left), SENSOR_QOS, raw=True
        )
        self._sub_r = self.create_subscription(
            Illuminance, topic.SENSOR_RIGHT, g(self._on_right), SENSOR_QOS, raw=True
        )
        self._sweeper = None
        self._load(self._p.scenario, self._p.runtime)
        self._ready = ReadinessReporter(self)
        self._report_ready()
        self.create_timer(0.05, g(self._report_ready), clock=self._steady)
        self.get_logger().info(
            f"controller: F = {self._model.connection!r}, "
            f"wheelbase {self._model.vehicle.wheelbase:g} m"
        )

    def _load(self, scenario: Scenario, runtime: Mapping[str, Any]) -> None:
        self._model = scenario.model
        self._twist = ScalarModel(scenario.model, scenario.step).twist
        # seconds as a float: a pair_timeout of 1e308 must not overflow an integer conversion
        self._pair_timeout = float(runtime["pair_timeout"])
        if self._sweeper is not None:
            self.destroy_timer(self._sweeper)
        self._sweeper = self.create_timer(
            timer_period(min(0.1, 0.5 * self._pair_timeout)),
            self._guard(self._sweep),
            clock=self._steady,
        )

    def _on_params(self, scenario: Scenario, runtime: Mapping[str, Any], changed: set[str]) -> None:
        self._load(scenario, runtime)
        if any(k.startswith("connection.") for k in changed):
            self.get_logger().info(f"F is now {self._model.connection!r}")

    def destroy_node(self) -> None:
        """Destroy the node; callbacks still queued by an executor become no-ops."""
        self._guard.close()
        super().destroy_node()

    @property
    def scenario(self) -> Scenario:
        """The controller's current scenario (F may have changed at run time)."""
        return self._p.scenario

    @property
    def published(self) -> dict[str, int]:
        """Messages published so far on ``cmd_vel`` and ``cmd_vel_stamped`` (as many)."""
        return {self._pub.topic_name: self.commands, self._pub_st.topic_name: self.commands}

    def _report_ready(self) -> None:
        """Publish ``~/ready``: both sensor readers and a command writer are matched."""
        subs, pubs = (self._sub_r, self._sub_l), (self._pub_st, self._pub)
        matched = {s.topic_name: s.get_publisher_count() for s in subs}
        matched |= {p.topic_name: p.get_subscription_count() for p in pubs}
        self._ready.update(
            all(matched[s.topic_name] for s in subs) and any(matched[p.topic_name] for p in pubs),
            matched,
        )

    # ---- pairing -------------------------------------------------------------------
    def _on_left(self, data: bytes) -> None:
        self._on_reading(data, self._left, self._right, right=False)

    def _on_right(self, data: bytes) -> None:
        self._on_reading(data, self._right, self._left, right=True)

    def _on_reading(self, data: bytes, mine: dict, others: dict, *, right: bool) -> None:
        """Keep a reading until its partner (same stamp) arrives, then command."""
        sub = self._sub_r if right else self._sub_l
        try:
            stamp, (reading,) = stamped_doubles(data, 1)  # header.stamp, illuminance
        except CdrError as exc:
            self.get_logger().error(
                f"unreadable message on {sub.topic_name}: {exc}", throttle_duration_sec=1.0
            )
            return
        n = sub.get_publisher_count()  # ~3 us; the reading's own topic is enough per pair
        if n > 1:
            # A second sensor publisher (another simulator, a fake sensor) may reuse the
            # simulator's stamps: a pair could mix its readings.  Answer nothing until one
            # publisher is left (the lockstep simulator then sends its pending pair again;
            # a reading waiting with this stamp may be a fake, so it goes too).  If the stamp
            # was answered already (from readings that came first, in the discovery race),
            # retract that answer with a NaN one, which the simulator reports as a conflict
            # (the episode is then irreproducible).
            self.withheld += 1
            self._left.pop(stamp, None)
            self._right.pop(stamp, None)
            if stamp in self._answered:
                self._poison(stamp)
            self.get_logger().error(
                f"{n} publishers on {sub.topic_name}: readings dropped until one is left "
                f"({self.withheld} so far)",
                throttle_duration_sec=2.0,
            )
            return
        if stamp in self._poisoned:
            self.duplicates += 1
            return
        other = others.pop(stamp, None)
        if other is None:
            if stamp in mine:
                # Two readings for one side and stamp: which belongs to the pair is unknown,
                # so the stamp gets no answer at all (the simulator times out and says so).
                self._poison(stamp)
                self.duplicates += 1
                self.get_logger().error(
                    f"two {'right' if right else 'left'} readings stamped "
                    f"{stamp / S_TO_NS:.9f} s: no answer for that stamp ({self.duplicates} "
                    "dropped so far); is another node publishing sensors?",
                    throttle_duration_sec=1.0,
                )
                return
            mine[stamp] = (reading, time.monotonic())
        elif right:
            self._command(reading, other[0], stamp)
        else:
            self._command(other[0], reading, stamp)

    def _poison(self, stamp: int) -> None:
        """Never answer ``stamp`` again; retract an answer already sent for it."""
        if stamp in self._poisoned:
            return
        self._poisoned.append(stamp)
        self._left.pop(stamp, None)
        self._right.pop(stamp, None)
        if stamp in self._answered:
            self._publish(stamp, math.nan, math.nan)

    def _command(self, s_r: float, s_l: float, stamp: int) -> None:
        if not (math.isfinite(s_r) and math.isfinite(s_l)):
            self.non_finite += 1
            self.get_logger().warning(
                f"non-finite reading at t = {stamp / S_TO_NS:.9f} s (right {s_r!r}, left {s_l!r}):"
                f" no command ({self.non_finite} so far)",
                throttle_duration_sec=1.0,
            )
            return
        v, omega = self._twist(s_r, s_l)
        self._answered.append(stamp)
        self.commands += 1
        self._publish(stamp, v, omega)

    def _publish(self, stamp: int, v: float, omega: float) -> None:
        """Publish the answer to the pair stamped ``stamp``: TwistStamped, then Twist.

        Each is written only while its publisher is matched with a subscription (both
        topics are volatile: unmatched, a message reaches no one, now or later).
        """
        if self._pub_st.get_subscription_count():
            set_sec, set_nsec, set_sv, set_sw = self._set_st
            sec, nsec = divmod(stamp, S_TO_NS)
            set_sec(sec)
            set_nsec(nsec)
            set_sv(v)
            set_sw(omega)
            self._pub_st.publish(self._cdr_st.data())
        if self._pub.get_subscription_count():
            self._set_v(v)
            self._set_w(omega)
            self._pub.publish(self._cdr.data())

    def _sweep(self) -> None:
        """Drop readings that waited longer than pair_timeout for their partner."""
        if not (self._left or self._right):
            return
        limit = time.monotonic() - self._pair_timeout
        dropped = []
        for side, pending in (("left", self._left), ("right", self._right)):
            for stamp in [s for s, (_, t) in pending.items() if t < limit]:
                del pending[stamp]
                dropped.append(f"{side}@{stamp / S_TO_NS:.9f}s")
        if dropped:
            self.unpaired_dropped += len(dropped)
            self.get_logger().warning(
                f"dropped {len(dropped)} unpaired reading(s) after pair_timeout = "
                f"{self._pair_timeout:g} s: {', '.join(dropped[:5])}"
                f"{' ...' if len(dropped) > 5 else ''} ({self.unpaired_dropped} so far)",
                throttle_duration_sec=1.0,
            )


def main(args: list[str] | None = None) -> int:
    """``ros2 run braitenberg_ros controller --ros-args --params-file SCENARIO``.

    Returns 0 on a clean stop (SIGINT / SIGTERM), 1 if the parameters are invalid.
    """
    return spin_node(ControllerNode, args, name="controller", errors=(ScenarioError,))


if __name__ == "__main__":
    sys.exit(main())
