# SPDX-License-Identifier: Apache-2.0
"""The simulator's robot for RViz and Foxglove: ``/tf``, ``/tf_static``, ``robot_description``.

* ``robot_description`` (std_msgs/msg/String, relative, latched as robot_state_publisher
  offers it): the URDF of :func:`braitenberg_ros.model.urdf.vehicle_urdf`, link names with
  the robot's frame prefix;
* ``/tf_static`` (tf2_msgs/msg/TFMessage, latched): ``base_link`` -> ``right_sensor``,
  ``left_sensor``, ``right_wheel``, ``left_wheel`` at
  :func:`~braitenberg_ros.model.urdf.mount_points` (the wheels at joint angle 0: the model
  has no wheel angle), stamped 0;
  with a frame prefix also ``map`` -> ``<prefix>odom`` (identity: every robot's odom is
  the one simulated world, REP-105's ``map``), so that a viewer shows several robots in
  one fixed frame ``map``;
* ``/tf``: ``odom`` -> ``base_link`` with every odom message, same stamp t_k, translation
  (x, y, 0) and the yaw quaternion (0, 0, sin(theta/2), cos(theta/2)).  Serialised once
  (:class:`~braitenberg_ros.bags.cdr.CdrTemplate`) and patched per step, as odom is, and,
  like odom, written only while a subscription is matched (volatile: unmatched, it would
  reach no one; :mod:`.world_output`).

Without ``tf2_msgs`` (not on PyPI) only ``robot_description`` is published, and one
warning at start-up says what is missing.
"""

from __future__ import annotations

from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from std_msgs.msg import String

from ...bags.cdr import CdrTemplate
from ...model.urdf import Frames, mount_points, vehicle_urdf
from ...model.vehicle import Vehicle
from ..frames import TF_MISSING_HINT, tf_message_type
from ..qos import DESCRIPTION_QOS, TF_QOS, TF_STATIC_QOS

__all__ = ["TfOutput"]


class TfOutput:
    """Publishers of a vehicle's transforms and robot model on ``node``.

    Parameters
    ----------
    node : Node
        The simulator.
    vehicle : Vehicle
        Its geometry (d, delta).
    frames : Frames
        The robot's frame names (with its prefix).
    publish_tf : bool or None
        Publish ``/tf`` and ``/tf_static``; None: where tf2_msgs is importable.

    Attributes
    ----------
    pub_tf, pub_static : Publisher or None
        None when TF is not published.
    note : str
        The start-up note ('' when TF is published).
    """

    def __init__(
        self, node: Node, vehicle: Vehicle, frames: Frames, publish_tf: bool | None
    ) -> None:
        self.frames = frames
        self.counts = {"tf": 0, "tf_static": 0, "description": 0}
        self.pub_description = node.create_publisher(String, "robot_description", DESCRIPTION_QOS)
        self.pub_description.publish(String(data=vehicle_urdf(vehicle, frames.prefix)))
        self.counts["description"] += 1
        self.pub_tf = self.pub_static = None
        tf_type, why = tf_message_type()
        self.note = ""
        if publish_tf is False:
            self.note = "publish_tf is false: no /tf, /tf_static (robot_description only)"
            node.get_logger().info(self.note)
            return
        if tf_type is None:
            self.note = (
                f"no /tf, /tf_static: tf2_msgs/msg/TFMessage is not importable "
                f"({why}); {TF_MISSING_HINT} (robot_description is published)"
            )
            node.get_logger().warning(self.note)
            return
        self.pub_tf = node.create_publisher(tf_type, "/tf", TF_QOS)
        self.pub_static = node.create_publisher(tf_type, "/tf_static", TF_STATIC_QOS)
        static = [
            _transform(frames.base_link, frames.prefix + child, xyz)
            for child, xyz in mount_points(vehicle).items()
        ]
        if frames.prefix:
            static.append(_transform("map", frames.odom, (0.0, 0.0, 0.0)))
        self.pub_static.publish(tf_type(transforms=static))
        self.counts["tf_static"] += 1
        odom = _transform(frames.odom, frames.base_link, (0.0, 0.0, 0.0))
        at = "transforms.0."
        self._cdr = CdrTemplate(
            tf_type(transforms=[odom]),
            {
                "sec": (at + "header.stamp.sec", "i"),
                "nsec": (at + "header.stamp.nanosec", "I"),
                "x": (at + "transform.translation.x", "d"),
                "y": (at + "transform.translation.y", "d"),
                "qz": (at + "transform.rotation.z", "d"),
                "qw": (at + "transform.rotation.w", "d"),
            },
        )
        self._set = [self._cdr.setter(f) for f in ("sec", "nsec", "x", "y", "qz", "qw")]

    @property
    def published(self) -> dict[str, int]:
        """Messages published so far, per fully qualified topic name."""
        out = {self.pub_description.topic_name: self.counts["description"]}
        if self.pub_tf is not None and self.pub_static is not None:
            out[self.pub_tf.topic_name] = self.counts["tf"]
            out[self.pub_static.topic_name] = self.counts["tf_static"]
        return out

    def pose(self, sec: int, nsec: int, x: float, y: float, qz: float, qw: float) -> None:
        """Publish ``odom -> base_link`` stamped (sec, nsec): (x, y, 0), (0, 0, qz, qw).

        Counted always; written only while a subscription is matched.
        """
        if self.pub_tf is None:
            return
        self.counts["tf"] += 1
        if not self.pub_tf.get_subscription_count():
            return
        set_sec, set_nsec, set_x, set_y, set_qz, set_qw = self._set
        set_sec(sec)
        set_nsec(nsec)
        set_x(x)
        set_y(y)
        set_qz(qz)
        set_qw(qw)
        self.pub_tf.publish(self._cdr.data())


def _transform(parent: str, child: str, xyz: tuple[float, float, float]) -> TransformStamped:
    t = TransformStamped(child_frame_id=child)
    t.header.frame_id = parent
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = xyz
    t.transform.rotation.w = 1.0
    return t
