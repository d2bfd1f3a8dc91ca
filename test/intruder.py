# SPDX-License-Identifier: Apache-2.0
"""An intruder on a lockstep run's topics, run as its own process by test_nodes_intruders.py.

``python intruder.py KIND [SECONDS [SCENARIO]]`` says it is up on ``/intruder_KIND/ready``
(the run's simulator waits for it: ``wait_for``), waits until it sees the run's first
sensor pair, then for SECONDS (default 1.5) does one of:

* ``stray_twist`` -- publishes Twists on ``cmd_vel`` (like ``ros2 topic pub``);
* ``nan_twist`` -- publishes NaN Twists on ``cmd_vel`` and NaN TwistStamped answers with
  a stamp no pair has on ``cmd_vel_stamped``;
* ``second_controller`` -- runs a second controller with a different F (a1 = 3);
* ``fake_sensors`` -- publishes its own sensor pairs (stamps between the simulator's);
* ``fake_sensors_same_stamps`` -- publishes sensor pairs with the simulator's own stamps
  (what a second simulator on the same topics does);
* ``slow_controller`` -- is THE controller, but answers step 10 of episode 1 only after
  0.5 s (later than the run's lockstep_timeout) and then answers normally.

Prints ``INTRUDED <n>`` (messages sent) and exits 0.
"""

from __future__ import annotations

import math
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Illuminance

from braitenberg_ros.model import load_scenario
from braitenberg_ros.nodes.controller import ControllerNode
from braitenberg_ros.nodes.params import scenario_overrides
from braitenberg_ros.nodes.qos import CMD_VEL_QOS, SENSOR_QOS, STATUS_QOS

FAKE = 5.0  # the fake sensors' reading


class SlowController(ControllerNode):
    """The vehicle's controller, but one answer comes after the lockstep timeout."""

    def __init__(self, *args, late_at: int, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._late_at = late_at
        self._answers = 0

    def _command(self, s_r: float, s_l: float, stamp: int) -> None:
        self._answers += 1
        if self._answers == self._late_at:
            time.sleep(1.0)  # the simulator times out and steps without this answer
        super()._command(s_r, s_l, stamp)


def main(kind: str, seconds: float, scenario: str) -> int:
    rclpy.init()
    node = Node(f"intruder_{kind}")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    seen: list[Illuminance] = []  # the simulator's readings (not our own fakes)
    node.create_subscription(
        Illuminance, "sensors/right", lambda m: m.illuminance != FAKE and seen.append(m), SENSOR_QOS
    )
    scn = load_scenario(scenario, {"duration": 0.5})
    extra: Node | None = None
    if kind == "slow_controller":
        extra = SlowController(parameter_overrides=scenario_overrides(scn), late_at=60)
        ex.add_node(extra)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(seen) < 200:
            ex.spin_once(timeout_sec=0.05)
        end = time.monotonic() + 1.0  # answer the last pair too
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        print(f"INTRUDED {len(seen)}", flush=True)
        return 0
    ready = node.create_publisher(DiagnosticArray, "~/ready", STATUS_QOS)
    ready.publish(
        DiagnosticArray(
            status=[DiagnosticStatus(name="intruder", values=[KeyValue(key="ready", value="true")])]
        )
    )
    while not seen:
        ex.spin_once(timeout_sec=0.05)
    sent = 0
    pub_t = node.create_publisher(Twist, "cmd_vel", CMD_VEL_QOS)
    pub_s = (
        node.create_publisher(TwistStamped, "cmd_vel_stamped", CMD_VEL_QOS)
        if kind == "nan_twist"
        else None
    )
    if kind == "second_controller":
        ov = scenario_overrides(scn.replace(**{"connection.a1": 3.0}))
        extra = ControllerNode("controller2", parameter_overrides=ov)
        ex.add_node(extra)
    pub_r = pub_l = None
    if kind.startswith("fake_sensors"):
        pub_r = node.create_publisher(Illuminance, "sensors/right", SENSOR_QOS)
        pub_l = node.create_publisher(Illuminance, "sensors/left", SENSOR_QOS)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
        if kind in ("stray_twist", "nan_twist"):
            msg = Twist()
            msg.linear.x = math.nan if kind == "nan_twist" else 0.9
            msg.angular.z = 2.0
            pub_t.publish(msg)
            sent += 1
        if pub_s is not None:
            st = TwistStamped()
            st.header.stamp.sec = seen[-1].header.stamp.sec
            st.header.stamp.nanosec = (seen[-1].header.stamp.nanosec + 3) % 1_000_000_000
            st.twist.linear.x = math.nan
            pub_s.publish(st)
            sent += 1
        if pub_r is not None and pub_l is not None:
            fake = Illuminance()
            sec, nsec = seen[-1].header.stamp.sec, seen[-1].header.stamp.nanosec
            if kind == "fake_sensors":  # between the simulator's stamps
                sec, nsec = divmod(sec * 1_000_000_000 + nsec + 500_000, 1_000_000_000)
            else:  # the next pair's stamp: a second simulator a step ahead
                sec, nsec = divmod(sec * 1_000_000_000 + nsec + 10_000_000, 1_000_000_000)
            fake.header.stamp.sec, fake.header.stamp.nanosec = sec, nsec
            fake.illuminance = FAKE
            pub_r.publish(fake)
            pub_l.publish(fake)
            sent += 2
    print(f"INTRUDED {sent}", flush=True)
    if extra is not None:
        extra.destroy_node()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(
        main(
            sys.argv[1],
            float(sys.argv[2]) if len(sys.argv) > 2 else 1.5,
            sys.argv[3] if len(sys.argv) > 3 else "config/fig3_moments.yaml",
        )
    )
