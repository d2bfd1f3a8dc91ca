# SPDX-License-Identifier: Apache-2.0
"""Every QoS profile of the braitenberg_ros nodes, in one place (turtlesim style).

* ``SENSOR_QOS`` and ``CMD_VEL_QOS`` -- reliable, keep-last :data:`STEP_DEPTH` (1000).
  In lockstep one sensor pair and one command are in flight between simulator and
  controller, but a recorder is not part of the ping-pong: the depth is its room to fall
  behind without a sample being overwritten; in real time it bounds a slow subscriber's
  backlog.
* ``CLOCK_QOS`` -- what rclpy's time source (``rclpy/time_source.py``) subscribes
  ``/clock`` with: best effort, keep last 1 (rclcpp's ``ClockQoS``), so every node with
  ``use_sim_time`` matches the simulator's publisher and a stale tick is never queued.
* ``EPISODE_QOS`` -- reliable + transient local ("latched") with depth 100, so a recorder
  that joins late still receives the start message of every recent episode.
* ``ODOM_QOS`` -- reliable, keep last :data:`STEP_DEPTH` (a recorder must not miss poses).
* ``TICK_QOS`` -- reliable, volatile, keep last :data:`STEP_DEPTH`: the time source's ticks and the
  followers' reports (:mod:`.simulator.time_source`); at most a few are in flight, none
  may be lost (``/clock`` itself stays best effort, depth 1, for every other node).
* ``STATUS_QOS`` -- reliable + transient local, keep last 1: a node's latest status (the
  recorder's ``~/ready``), delivered to whoever subscribes, however late.
* ``TF_QOS`` and ``TF_STATIC_QOS`` -- as tf2_ros's broadcasters (jazzy): ``/tf``
  reliable, keep last :data:`STEP_DEPTH` (deeper than tf2_ros's 100, as every per-step
  topic); ``/tf_static`` reliable + transient local, keep last 1, so a tf2 listener (RViz,
  ``tf2_echo``) that starts later still gets the static transforms.
  ``DESCRIPTION_QOS`` -- ``robot_description`` as robot_state_publisher offers it
  (transient local, keep last 1).

A recorder subscribes with :func:`adapt_qos` (rosbag2's rule, ``rosbag2_transport``
``Recorder`` / ``qos.cpp``): reliable only if every publisher offers reliable, transient
local only if every publisher offers it, so it matches every publisher it records.
"""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

__all__ = [
    "CLOCK_QOS",
    "CMD_VEL_QOS",
    "DESCRIPTION_QOS",
    "EPISODE_QOS",
    "ODOM_QOS",
    "RECORD_DEPTH",
    "SENSOR_QOS",
    "STATUS_QOS",
    "STEP_DEPTH",
    "TF_QOS",
    "TF_STATIC_QOS",
    "TICK_QOS",
    "adapt_qos",
    "qos_compatible",
]

#: A recorder's queue depth: deep enough that a busy executor never drops a reliable
#: message, and that a late subscriber gets every latched episode start.
RECORD_DEPTH = 1000
#: History of the per-step writers (sensors, commands, odom, /tf).  Reliable keep-last
#: overwrites a sample a slow reader has not acknowledged once the history is full: in
#: lockstep the controller paces the run, so a recorder that falls behind (a loaded
#: machine) must have room; 1000 steps is 10 s of a 0.01 s run, a few hundred kB.
STEP_DEPTH = 1000


def _reliable(depth: int = STEP_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth``: lossless for the lockstep ping-pong."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


#: sensors/left, sensors/right (sensor_msgs/msg/Illuminance).
SENSOR_QOS = _reliable()

#: cmd_vel (geometry_msgs/msg/Twist).
CMD_VEL_QOS = _reliable()

#: odom (nav_msgs/msg/Odometry).
ODOM_QOS = _reliable()

#: /clock (rosgraph_msgs/msg/Clock): ROS's clock profile.
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)

#: /braitenberg/tick and /braitenberg/stepped: lossless, like the lockstep ping-pong.
TICK_QOS = _reliable()

#: episode (diagnostic_msgs/msg/DiagnosticArray): latched.
EPISODE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

#: ~/ready of the recorder (diagnostic_msgs/msg/DiagnosticArray): latched, latest only.
STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

#: /tf (tf2_msgs/msg/TFMessage): tf2_ros.TransformBroadcaster's profile, deeper history.
TF_QOS = _reliable()

#: /tf_static: tf2_ros.StaticTransformBroadcaster's profile (latched, latest only).
TF_STATIC_QOS = STATUS_QOS

#: robot_description (std_msgs/msg/String): latched, latest only (robot_state_publisher).
DESCRIPTION_QOS = STATUS_QOS


def adapt_qos(offered: Sequence[QoSProfile], depth: int = RECORD_DEPTH) -> QoSProfile:
    """Return a subscription profile that matches every offered publisher profile.

    Reliable only if every publisher is reliable; transient local only if every publisher
    is (rosbag2's rule); keep last ``depth``.  With no publisher known yet: best effort,
    volatile (matches anything).
    """
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def qos_compatible(sub: QoSProfile, offered: Sequence[QoSProfile]) -> bool:
    """Whether a subscription with profile ``sub`` matches every offered profile."""
    for q in offered:
        if (
            sub.reliability == ReliabilityPolicy.RELIABLE
            and q.reliability != ReliabilityPolicy.RELIABLE
        ):
            return False
        if (
            sub.durability == DurabilityPolicy.TRANSIENT_LOCAL
            and q.durability != DurabilityPolicy.TRANSIENT_LOCAL
        ):
            return False
    return True
