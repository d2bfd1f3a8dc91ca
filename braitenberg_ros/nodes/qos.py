# SPDX-License-Identifier: Apache-2.0
"""Every QoS profile of the braitenberg_ros nodes, in one place (turtlesim style).

* ``SENSOR_QOS`` and ``CMD_VEL_QOS`` -- reliable, keep-last with a deep queue.  In
  lockstep at most one sensor pair and one command are in flight, so depth 100 can never
  overflow and no sample is lost; in real time the depth only bounds the backlog of a slow
  subscriber.
* ``CLOCK_QOS`` -- what rclpy's time source (``rclpy/time_source.py``) subscribes
  ``/clock`` with: best effort, keep last 1 (rclcpp's ``ClockQoS``), so every node with
  ``use_sim_time`` matches the simulator's publisher and a stale tick is never queued.
* ``EPISODE_QOS`` -- reliable + transient local ("latched") with depth 100, so a recorder
  that joins late still receives the start message of every recent episode.
* ``ODOM_QOS`` -- reliable, keep last 100 (a recorder must not miss poses).
* ``STATUS_QOS`` -- reliable + transient local, keep last 1: a node's latest status (the
  recorder's ``~/ready``), delivered to whoever subscribes, however late.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

__all__ = ["CLOCK_QOS", "CMD_VEL_QOS", "EPISODE_QOS", "ODOM_QOS", "SENSOR_QOS", "STATUS_QOS"]


def _reliable(depth: int = 100) -> QoSProfile:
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
